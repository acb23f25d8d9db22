"""Deck pieces and dump reading that LIGGGHTS and LAMMPS (its parent code) share word for word."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd

from ..scenarios import Scenario
from ..scenarios.model import Domain, Probe
from ..scenarios.packing import Contacts, Packing, check_contacts
from . import layers as layer_files
from .base import EngineEvent, ReadError
from .results import WALL_COLUMNS, Results
from .text import num

# What each adapter keeps for itself: ghost velocities (LIGGGHTS `communicate single vel yes`,
# LAMMPS `comm_modify vel yes`), the contact model and material tables, walls and their forces,
# and the dump format keyword (see dump_lines). Everything here ran unchanged on LIGGGHTS 3.8.0
# and LAMMPS 20220106: units, atom style, read_data with Velocities (omega included), neighbor,
# fix gravity / viscous / nve/sphere, dump custom attributes, thermo_modify lost error.

#: the data file that holds the particles (box, types, radii, densities, positions, velocities)
DATA_FILE = "particles.data"

#: probe field -> per-atom attributes of ``dump custom`` (the same names in both codes)
DUMP_ATTRIBUTES = {
    "position": ("x", "y", "z"),
    "velocity": ("vx", "vy", "vz"),
    "angular_velocity": ("omegax", "omegay", "omegaz"),
    "force": ("fx", "fy", "fz"),
    "torque": ("tqx", "tqy", "tqz"),
}
#: dump attribute -> canonical Results column
CANONICAL = {
    "x": "x", "y": "y", "z": "z", "vx": "vx", "vy": "vy", "vz": "vz",
    "omegax": "wx", "omegay": "wy", "omegaz": "wz",
    "fx": "fx", "fy": "fy", "fz": "fz", "tqx": "tx", "tqy": "ty", "tqz": "tz",
}
#: printf format of every float written by a dump: 17 significant digits round-trip a double
FULL_PRECISION = "%.17g"


# ----------------------------------------------------------------------------- deck pieces
def typed_materials(sc: Scenario) -> list:
    """The scene's materials in atom-type order (type k + 1 is item k): those a particle or a wall uses,
    in the scenario's order, then the unused ones. LIGGGHTS stops a run whose smallest used type is
    not 1 ("Atom types must start from 1 for granular simulations", properties.cpp): a scene may
    list a material nothing is made of first."""
    used = {p.material for p in sc.particles} | {w.material for w in sc.walls}
    return [m for m in sc.materials if m.name in used] + [m for m in sc.materials if m.name not in used]


def material_types(sc: Scenario) -> dict[str, int]:
    """Material name -> atom type (1-based, in :func:`typed_materials` order; walls use them too)."""
    return {m.name: k + 1 for k, m in enumerate(typed_materials(sc))}


def boundary_line(domain: Domain) -> str:
    """``boundary``: ``p`` on periodic axes, ``f`` elsewhere (an atom leaving is an error, not lost)."""
    return "boundary " + " ".join("p" if per else "f" for per in domain.periodic)


def title_line(sc: Scenario) -> str:
    """The deck's first line: the scene's hash, timestep and length (no scenario string)."""
    if sc.stages:
        return (f"# demxval: scenario {sc.content_hash()}, dt = {num(sc.dt)} s, {len(sc.stages)} stages, "
                f"at most {sc.n_steps} steps")
    return f"# demxval: scenario {sc.content_hash()}, dt = {num(sc.dt)} s, {sc.n_steps} steps"


def header_lines(sc: Scenario, atom_style: str = "sphere") -> list[str]:
    """Units, atom style and boundaries: everything before the particles are read."""
    return [
        "units si",
        "dimension 3",
        f"atom_style {atom_style}",
        "atom_modify map array",
        boundary_line(sc.domain),
        "newton off",
    ]


def read_data_lines() -> list[str]:
    """Create the box and the particles from :data:`DATA_FILE` (see :func:`data_file`)."""
    return [f"read_data {DATA_FILE}"]


def data_file(sc: Scenario, molecules: np.ndarray | None = None, n_types: int | None = None) -> str:
    """The data file (``atom_style sphere``): box from ``scenario.domain``, one atom per particle.

    Atom ``i + 1`` is ``scenario.particles[i]``; ``Atoms`` lines are ``id type diameter density x y
    z`` and ``Velocities`` lines ``id vx vy vz wx wy wz``. No scenario string is written.
    ``molecules`` (one integer per particle): the ``atom_style hybrid sphere molecular`` form instead,
    ``id type x y z diameter density molecule``. ``n_types``: the atom types the deck defines
    (default: one per material).
    """
    types = material_types(sc)
    lo, hi = sc.domain.lo, sc.domain.hi
    lines = ["demxval particles (atom_style sphere, SI units)", "",
             f"{len(sc.particles)} atoms", f"{n_types or len(types)} atom types", ""]
    lines += [f"{num(lo[k])} {num(hi[k])} {a}lo {a}hi" for k, a in enumerate("xyz")]
    lines += ["", "Atoms", ""]
    for i, p in enumerate(sc.particles):
        rho = sc.material(p.material).density
        pos = " ".join(num(c) for c in p.position)
        if molecules is None:
            lines.append(f"{i + 1} {types[p.material]} {num(2.0 * p.radius)} {num(rho)} {pos}")
        else:
            lines.append(f"{i + 1} {types[p.material]} {pos} {num(2.0 * p.radius)} {num(rho)} {int(molecules[i])}")
    lines += ["", "Velocities", ""]
    for i, p in enumerate(sc.particles):
        vel = " ".join(num(c) for c in (*p.velocity, *p.angular_velocity))
        lines.append(f"{i + 1} {vel}")
    return "\n".join(lines) + "\n"


def neighbor_skin(sc: Scenario) -> float:
    """Neighbour skin: half the smallest radius (a list is rebuilt when an atom moves R_min / 4)."""
    return 0.5 * float(sc.radii().min())


def neighbor_lines(sc: Scenario) -> list[str]:
    """Binned neighbour lists, checked every step so that no contact is ever missed."""
    return [f"neighbor {num(neighbor_skin(sc))} bin", "neigh_modify delay 0 every 1 check yes"]


def body_force_lines(sc: Scenario) -> list[str]:
    """``fix gravity`` and ``fix viscous`` (F = -gamma v), each only when the scene has it."""
    lines = []
    if sc.gravity is not None:
        g = np.array(sc.gravity.acceleration, dtype=float)
        mag = float(np.linalg.norm(g))
        if mag > 0.0:  # a zero vector has no direction; zero gravity needs no command
            vec = " ".join(num(c / mag) for c in g)
            lines.append(f"fix gravity all gravity {num(mag)} vector {vec}")
    if sc.drag is not None and "stage.drag" not in sc.features():  # else each code's staged drag lines
        lines.append(f"fix drag all viscous {num(sc.drag.coefficient)}")
    return lines


def stage_gammas(sc: Scenario) -> list[float]:
    """Per stage the drag coefficient acting in it [kg/s] (0.0: none)."""
    return [sc.stage_drag(st) or 0.0 for st in sc.stages]


def integrate_lines(sc: Scenario) -> list[str]:
    """Velocity Verlet for spheres (translation and rotation) at ``scenario.dt``."""
    return ["fix integrate all nve/sphere", f"timestep {num(sc.dt)}"]


def probe_file(k: int) -> str:
    """Dump file of probe ``k`` (index in ``scenario.probes``)."""
    return f"probe{k}.dump"


def particle_attributes(probe: Probe) -> list[str]:
    """``dump custom`` attributes for a particle probe: ``id`` then the probed fields."""
    return ["id"] + [a for f in probe.fields for a in DUMP_ATTRIBUTES[f]]


def dump_lines(dump_id: str, every: int, filename: str, attributes: list[str], format_keyword: str,
               group: str = "all") -> list[str]:
    """A ``dump custom`` of ``group`` sorted by id, ids as integers and every float at :data:`FULL_PRECISION`.

    ``format_keyword`` is where the codes differ: ``"format"`` in LIGGGHTS 3.x, ``"format line"``
    in LAMMPS since 2016; both then take one format string for the whole line.
    """
    fmt = " ".join(["%d"] + [FULL_PRECISION] * (len(attributes) - 1))
    return [
        f"dump {dump_id} {group} custom {int(every)} {filename} {' '.join(attributes)}",
        f'dump_modify {dump_id} sort id {format_keyword} "{fmt}"',
    ]


def output_lines(sc: Scenario, wall_attributes: list[str], format_keyword: str) -> list[str]:
    """One full-precision ``dump custom`` per particles or walls probe, file ``probe<k>.dump``; a walls
    probe dumps ``wall_attributes`` (each code's per-atom wall forces); layers probes: :func:`layer_lines`."""
    lines = []
    for k, probe in enumerate(sc.probes):
        if probe.kind == "layers":
            continue
        attrs = particle_attributes(probe) if probe.kind == "particles" else wall_attributes
        lines += dump_lines(f"probe{k}", probe.every, probe_file(k), attrs, format_keyword)
    return lines


def particle_output_lines(sc: Scenario, format_keyword: str) -> list[str]:
    """The particle probes' dumps alone: a staged deck records its walls by other means."""
    return [ln for k, p in enumerate(sc.probes) if p.kind == "particles"
            for ln in dump_lines(f"probe{k}", p.every, probe_file(k), particle_attributes(p), format_keyword)]


def run_lines(sc: Scenario) -> list[str]:
    """Thermo output (at start and end only; lost atoms are an error) and the run itself."""
    return [
        "thermo_style custom step atoms ke",
        f"thermo {sc.n_steps}",
        "thermo_modify lost error norm no",
        f"run {sc.n_steps}",
    ]


# ----------------------------------------------------------------------------- reading dumps
def expected_steps(sc: Scenario, every: int, last_step: int | None = None) -> np.ndarray:
    """Steps a dump every ``every`` steps writes over the run: 0, every, 2 every, ... <= the last
    step (``n_steps``, or where a staged run's last stage ended)."""
    last = sc.n_steps if last_step is None else last_step
    return np.arange(0, last + 1, every, dtype=np.int64)


def read_dump(path: Path, engine: str) -> tuple[np.ndarray, list[str], np.ndarray]:
    """Parse a ``dump custom`` text file.

    Returns
    -------
    steps : numpy.ndarray
        Timestep of each snapshot, shape (F,).
    columns : list of str
        Attribute names of the ``ITEM: ATOMS`` header.
    data : numpy.ndarray
        Shape (F, N, C): snapshot, atom line, column.

    Raises
    ------
    ReadError
        If the file is missing, empty, or a snapshot is malformed or truncated.
    """
    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        raise ReadError(f"{engine} wrote no {Path(path).name} in {Path(path).parent}: "
                        "the run stopped before its first output (see stdout.log)") from None
    chunks = [c for c in text.split("ITEM: TIMESTEP\n") if c.strip()]
    if not chunks:
        raise ReadError(f"{path} is empty: {engine} stopped before writing a snapshot (see stdout.log)")
    steps, frames, columns = [], [], None
    for c in chunks:
        step, cols, block = _snapshot(c, path)
        if columns is None:
            columns = cols
        elif cols != columns:
            raise ReadError(f"{path}: snapshot at step {step} has columns {cols}, expected {columns}")
        steps.append(step)
        frames.append(block)
    if len({b.shape for b in frames}) != 1:
        raise ReadError(f"{path}: the number of atoms changes between snapshots (atoms lost?)")
    return np.array(steps, dtype=np.int64), columns, np.stack(frames)


def _snapshot(chunk: str, path: Path) -> tuple[int, list[str], np.ndarray]:
    """One snapshot (the text after ``ITEM: TIMESTEP``): step, columns, (N, C) array."""
    lines = chunk.splitlines()
    try:
        step, n = int(lines[0]), int(lines[2])
        head = next(k for k, ln in enumerate(lines) if ln.startswith("ITEM: ATOMS"))
        cols = lines[head].split()[2:]
        body = lines[head + 1: head + 1 + n]
        values = np.array(" ".join(body).split(), dtype=float)
        if len(body) != n or values.size != n * len(cols):
            raise ValueError(f"{len(body)} of {n} atom lines")
        return step, cols, values.reshape(n, len(cols))
    except (ValueError, IndexError, StopIteration) as exc:
        raise ReadError(f"{path}: malformed or truncated snapshot ({exc}); was the run cut short?") from None


def check_steps(sc: Scenario, steps: np.ndarray, every: int, path: Path, engine: str,
                last_step: int | None = None) -> None:
    """Raise :class:`ReadError` unless the dump holds exactly the snapshots of a complete run."""
    want = expected_steps(sc, every, last_step)
    if steps.shape == want.shape and np.array_equal(steps, want):
        return
    last = int(steps[-1]) if steps.size else -1
    raise ReadError(f"{path}: {engine} output has {steps.size} snapshots up to step {last}, "
                    f"expected {want.size} up to step {int(want[-1])} (every {every}): incomplete run")


def particle_table(sc: Scenario, probe: Probe, path: Path, engine: str, last_step: int | None = None) -> pd.DataFrame:
    """A particle probe's dump as a canonical table (step, time, id, then the probed columns).

    ``last_step``: where a staged run ended (its snapshots every ``probe.every`` steps up to there).
    """
    steps, columns, data = read_dump(path, engine)
    check_steps(sc, steps, probe.every, path, engine, last_step)
    want = particle_attributes(probe)
    missing = [a for a in want if a not in columns]
    if missing:
        raise ReadError(f"{path}: columns {missing} missing (has {columns})")
    f, n, _ = data.shape
    ids = data[:, :, columns.index("id")].astype(np.int64) - 1
    if not all(np.array_equal(ids[k], np.arange(n)) for k in range(f)) or n != len(sc.particles):
        raise ReadError(f"{path}: atom ids are not 1..{len(sc.particles)} in every snapshot")
    table = {"step": np.repeat(steps, n), "time": np.repeat(steps * sc.dt, n), "id": ids.ravel()}
    for a in want[1:]:
        table[CANONICAL[a]] = data[:, :, columns.index(a)].ravel()
    return pd.DataFrame(table)


def merge_tables(tables: list[pd.DataFrame]) -> pd.DataFrame:
    """Several particle probes as one table: rows united by (step, id), first value kept."""
    if len(tables) == 1:
        return tables[0]
    merged = pd.concat(tables, ignore_index=True).groupby(["step", "id"], as_index=False, sort=True).first()
    return merged[[c for c in ["step", "time", "id", *CANONICAL.values()] if c in merged.columns]]


# ----------------------------------------------------------------------------- wall forces
def wall_force_table(sc: Scenario, probe: Probe, path: Path, engine: str,
                     columns: list[list[tuple[str, str, str]]]) -> pd.DataFrame:
    """Force of the particles on each wall from a dump of the walls' per-atom forces on the particles.

    ``columns[j]`` lists, for wall ``j``, the (x, y, z) dump columns of each of its fixes (LIGGGHTS
    ``store_force``, LAMMPS ``contacts``); the wall's force is minus their sum over all atoms.
    Rows: step, time, wall (its name), position (0: fixed walls), fx, fy, fz.
    """
    steps, have, data = read_dump(path, engine)
    check_steps(sc, steps, probe.every, path, engine)
    rows = []
    for j, w in enumerate(sc.walls):
        force = np.zeros((steps.size, 3))
        for triple in columns[j]:
            try:
                idx = [have.index(c) for c in triple]
            except ValueError:
                raise ReadError(f"{path}: no force columns {list(triple)} for wall {j} (has {have})") from None
            force -= data[:, :, idx].sum(axis=1)
        rows.append(pd.DataFrame({"step": steps, "time": steps * sc.dt, "wall": w.name, "position": 0.0,
                                  "fx": force[:, 0], "fy": force[:, 1], "fz": force[:, 2]}))
    return pd.concat(rows, ignore_index=True)


def sort_walls(sc: Scenario, table: pd.DataFrame) -> pd.DataFrame:
    """One row per (step, wall), by step then in the scenario's wall order."""
    order = {w.name: j for j, w in enumerate(sc.walls)}
    table = table.drop_duplicates(["step", "wall"])
    return table.sort_values(["step", "wall"], key=lambda s: s.map(order) if s.name == "wall" else s,
                             kind="stable").reset_index(drop=True)


def probe_results(sc: Scenario, workdir: Path, engine: str, wall_table, version: str) -> Results:
    """Results of a single run from its probe dumps (``version``: the engine's, from its log).

    ``wall_table(sc, probe, path)`` reads a walls probe (each code names its force columns).
    """
    particles, walls = [], []
    for k, probe in enumerate(sc.probes):
        path = workdir / probe_file(k)
        if probe.kind == "particles":
            particles.append(particle_table(sc, probe, path, engine))
        elif probe.kind == "walls":
            walls.append(wall_table(sc, probe, path))
    table = merge_tables(particles) if particles else pd.DataFrame(columns=["step", "time", "id"])
    wall_df = sort_walls(sc, pd.concat(walls, ignore_index=True)) if walls else None
    if wall_df is None or wall_df.empty:
        wall_df = pd.DataFrame(columns=list(WALL_COLUMNS))
    return Results(engine, table, wall_df, {"dt": float(sc.dt), "n_steps": sc.n_steps, "version": version,
                                            "loop_time": loop_time(workdir)},
                   layers=read_layers(sc, workdir, engine, sc.n_steps))


def logged_banner(workdir: Path, log: str, banner: re.Pattern) -> re.Match | None:
    """``banner`` in the head of the run's screen output, else of its log file (None if in neither)."""
    for name in ("stdout.log", log):
        try:
            head = (workdir / name).read_text(errors="replace")[:2000]
        except FileNotFoundError:
            continue
        match = banner.search(head)
        if match:
            return match
    return None


# ----------------------------------------------------------------------------- staged runs
# Both decks run a staged scene the same way (one init, then `run ... pre no` stage after stage),
# print a line per stage end to STAGES_FILE and `write_dump` each stage's end state; they differ
# in how walls move and are recorded, which each adapter reads itself.

STAGES_FILE = "stages.txt"
#: end-of-stage state, one line per atom at full precision
STATE_ATTRIBUTES = ("id", "x", "y", "z", "vx", "vy", "vz", "omegax", "omegay", "omegaz")


def stage_dump(k: int) -> str:
    """End-of-stage state of stage ``k`` (one `write_dump`)."""
    return f"stage{k}.dump"


def record_every(sc: Scenario, stage) -> int:
    """Steps between wall records of a stage: its ``record_every``, else stage_steps // 100 (>= 1)."""
    return stage.record_every or max(1, sc.stage_steps(stage) // 100)


def stage_log(path: Path, engine: str) -> list[list[str]]:
    """The words of each line of a run's :data:`STAGES_FILE`; :class:`ReadError` if it has none."""
    try:
        return [ln.split() for ln in path.read_text().splitlines() if ln.strip()]
    except FileNotFoundError:
        raise ReadError(f"{engine} wrote no {path.name} in {path.parent}: the run stopped before the end of "
                        "its first stage (see stdout.log)") from None


def stage_end(words: list[str], path: Path) -> dict:
    """A stage end line ``end k start end how ...`` as a dict (k, start, end, how)."""
    if len(words) >= 5 and words[4] in ("until", "duration"):
        try:
            return {"k": int(words[1]), "start": int(float(words[2])), "end": int(float(words[3])), "how": words[4]}
        except ValueError:
            pass
    raise ReadError(f"{path}: garbled stage end line {' '.join(words)[:200]!r}")


def check_all_ended(sc: Scenario, ends: list[dict], path: Path) -> None:
    """Raise :class:`ReadError` unless the log has an end line for every stage, in order."""
    if [e["k"] for e in ends] != list(range(len(sc.stages))):
        raise ReadError(f"{path}: {len(ends)} of {len(sc.stages)} stages ended: incomplete run (see stdout.log)")


def wrap(position: np.ndarray, sc: Scenario) -> np.ndarray:
    """Positions folded into the box along periodic axes (both codes fold them only when they re-neighbour)."""
    out = position.copy()
    for a, periodic in enumerate(sc.domain.periodic):
        if periodic:
            lo, hi = sc.domain.lo[a], sc.domain.hi[a]
            out[:, a] = np.where(out[:, a] < lo, out[:, a] + (hi - lo), out[:, a])
            out[:, a] = np.where(out[:, a] >= hi, out[:, a] - (hi - lo), out[:, a])
    return out


def stage_state(sc: Scenario, workdir: Path, k: int, step: int, engine: str) -> tuple[np.ndarray, ...]:
    """Positions (folded into the box), velocities and angular velocities dumped at the end of stage k."""
    path = workdir / stage_dump(k)
    steps, cols, data = read_dump(path, engine)
    if steps.size != 1 or int(steps[0]) != step or data.shape[1] != len(sc.particles) or \
            cols != list(STATE_ATTRIBUTES):
        raise ReadError(f"{path}: expected one snapshot of {len(sc.particles)} atoms at step {step} "
                        f"with columns {list(STATE_ATTRIBUTES)}")
    snap = data[0]
    if not np.array_equal(snap[:, 0].astype(np.int64), np.arange(1, len(sc.particles) + 1)):
        raise ReadError(f"{path}: atom ids are not 1..{len(sc.particles)}")
    return wrap(snap[:, 1:4], sc), snap[:, 4:7].copy(), snap[:, 7:10].copy()


def stage_packing(sc: Scenario, workdir: Path, k: int, step: int, walls: list[dict], engine: str,
                  version: str, contacts: Contacts | None = None) -> Packing:
    """The neutral packing at the end of stage k: its dumped state, ``walls`` (where they are) and
    the stage's contact table (None: the stage asked for none)."""
    position, velocity, angular_velocity = stage_state(sc, workdir, k, step, engine)
    meta = {"scenario": sc.content_hash(), "scenario_name": sc.meta.name, "engine": engine,
            "engine_version": version, "stage": sc.stages[k].name, "step": step, "time": step * sc.dt}
    return Packing(np.array(sc.domain.lo, float), np.array(sc.domain.hi, float), tuple(sc.domain.periodic),
                   [p.material for p in sc.particles], sc.radii(), position, velocity, angular_velocity, walls, meta,
                   contacts)


# ----------------------------------------------------------------------------- contact tables
# A stage with ``contacts = true`` ends with two more one-shot dumps: its pair contacts (a `dump
# local` of a local compute made current at the run's last step) and every particle's force from
# each wall (the walls' per-atom store_force / contacts arrays). A sphere touches a plane at one
# point, so a particle's force from one wall is that one contact's force.

def contact_pairs_file(k: int) -> str:
    """Stage k's pair contacts (`write_dump ... local`): per contact the two atom ids, |Fn| and |Ft| inputs."""
    return f"contacts{k}.pairs"


def contact_walls_file(k: int) -> str:
    """Stage k's per-atom wall forces (`write_dump ... custom`, sorted by id)."""
    return f"contacts{k}.walls"


def contact_outputs(sc: Scenario) -> tuple[str, ...]:
    """The contact files a staged deck writes (the stages that ask for a table)."""
    return tuple(f(k) for k, st in enumerate(sc.stages) if st.contacts is not None
                 for f in ((contact_pairs_file, contact_walls_file) if sc.walls else (contact_pairs_file,)))


def read_local_dump(path: Path, step: int, engine: str) -> np.ndarray:
    """The one snapshot of a ``dump local`` file at ``step``: its entries, shape (M, C) (M may be 0)."""
    try:
        lines = Path(path).read_text().splitlines()
    except FileNotFoundError:
        raise ReadError(f"{engine} wrote no {Path(path).name} in {Path(path).parent} (see stdout.log)") from None
    try:
        head = next(k for k, ln in enumerate(lines) if ln.startswith("ITEM: ENTRIES"))
        got, n = int(lines[1]), int(lines[3])
        ncol = len(lines[head].split()) - 2
        body = lines[head + 1:]
        values = np.array(" ".join(body).split(), dtype=float)
        if got != step or len(body) != n or values.size != n * ncol:
            raise ValueError(f"step {got} (expected {step}), {len(body)} of {n} entries")
        return values.reshape(n, ncol)
    except (ValueError, IndexError, StopIteration) as exc:
        raise ReadError(f"{path}: not one local snapshot ({exc}); was the run cut short?") from None


def contacts_table(sc: Scenario, ids: np.ndarray, fn: np.ndarray, ft: np.ndarray,
                   wall_force: np.ndarray) -> Contacts:
    """The packing's contact table from an engine's pair rows and per-atom wall forces.

    ``ids`` (M, 2): the atom ids (1-based) of each pair contact, ``fn``, ``ft`` its |Fn| and |Ft|
    [N]; ``wall_force`` (N, W, 3): the force wall k puts on each particle [N]. A particle with a
    non-zero force from wall k has one contact with it: |Fn| = |F . n_k|, |Ft| = |F - (F . n_k) n_k|.
    Rows come out sorted by (i, j), walls (j = -1 - k) first for each i.
    """
    i, j = np.sort(ids.astype(np.int64) - 1, axis=1).T
    parts = [(i, j, fn, ft)]
    for k, w in enumerate(sc.walls):
        f = wall_force[:, k, :]
        touching = np.flatnonzero(np.any(f != 0.0, axis=1))
        normal = np.array(w.normal, float) / np.linalg.norm(w.normal)
        f_n = f[touching] @ normal
        f_t = f[touching] - np.outer(f_n, normal)
        parts.append((touching, np.full(len(touching), -1 - k), np.abs(f_n), np.linalg.norm(f_t, axis=1)))
    i, j, fn, ft = (np.concatenate([p[c] for p in parts]) for c in range(4))
    order = np.lexsort((j, i))
    table = Contacts(i[order].astype(np.int64), j[order].astype(np.int64), fn[order].astype(float),
                     ft[order].astype(float))
    return check_contacts(table, len(sc.particles), len(sc.walls))


def read_wall_forces(sc: Scenario, path: Path, step: int, engine: str,
                     columns: list[list[tuple[str, str, str]]]) -> np.ndarray:
    """Per-atom wall forces at a stage end, (N, W, 3): wall k's force is the sum of its ``columns[k]``
    (groups of 3 dump columns: one per fix of that wall) in the file's `write_dump custom`; a scene
    without walls reads no file."""
    if not columns:
        return np.zeros((len(sc.particles), 0, 3))
    steps, cols, data = read_dump(path, engine)
    if steps.size != 1 or int(steps[0]) != step or data.shape[1] != len(sc.particles):
        raise ReadError(f"{path}: expected one snapshot of {len(sc.particles)} atoms at step {step}")
    snap = data[0]
    if not np.array_equal(snap[:, 0].astype(np.int64), np.arange(1, len(sc.particles) + 1)):
        raise ReadError(f"{path}: atom ids are not 1..{len(sc.particles)}")
    try:
        return np.stack([sum(snap[:, [cols.index(c) for c in group]] for group in groups)
                         for groups in columns], axis=1)
    except ValueError:
        raise ReadError(f"{path}: columns {cols} are not the wall forces {columns}") from None


def staged_results(sc: Scenario, workdir: Path, engine: str, ends: list[dict], walls: pd.DataFrame,
                   packings: dict, version: str) -> Results:
    """Results of a staged run: the walls table, the packings, the particle probes and meta["stages"]."""
    last = ends[-1]["end"]
    tables = [particle_table(sc, p, workdir / probe_file(k), engine, last)
              for k, p in enumerate(sc.probes) if p.kind == "particles"]
    particles = merge_tables(tables) if tables else pd.DataFrame(columns=["step", "time", "id"])
    stages = [{"name": st.name, "kind": st.kind, "start_step": e["start"], "end_step": e["end"],
               "ended_by": e["how"]} for st, e in zip(sc.stages, ends)]
    # n_steps: the steps run (an until may end a stage early), as every adapter reports it
    meta = {"dt": float(sc.dt), "n_steps": last, "steps": last, "version": version, "stages": stages,
            "loop_time": loop_time(workdir)}
    return Results(engine, particles, walls, meta, packings, read_layers(sc, workdir, engine, last))


# ----------------------------------------------------------------------------- layers probes
# Both codes sum each cell of the layers probes (adapters/layers.py) into the global vector of one
# compute, ``c_dx_lsum`` (element c: cell c), each in its own way; the outputs are the same: per probe a
# one-atom dump every ``every`` steps of one atom-style variable per cell it reads, at 17 digits.

LAYER_SUMS = "dx_lsum"
#: the one-atom group the layer dumps are written from
LAYER_GROUP = "dx_lrec"


def layer_lines(sc: Scenario, plan, format_keyword: str) -> list[str]:
    """Per cell an atom-style variable of its sum, and per layers probe a one-atom dump of its cells'
    variables every ``every`` steps (file :func:`layers.probe_file`, ``dump``)."""
    if plan is None:
        return []
    used = sorted({int(c) for pc in plan.probes for c in pc.cells})
    lines = [f"variable dx_lc{c} atom c_{LAYER_SUMS}[{c}]" for c in used] + [f"group {LAYER_GROUP} id 1"]
    for pc in plan.probes:
        attrs = ["id", *(f"v_dx_lc{int(c)}" for c in pc.cells)]
        lines += dump_lines(f"dx_l{pc.index}", pc.every, layer_files.probe_file(pc.index, "dump"), attrs,
                            format_keyword, LAYER_GROUP)
    return lines


def layer_outputs(sc: Scenario) -> tuple[str, ...]:
    """The layer dumps a deck writes."""
    return tuple(layer_files.probe_file(k, "dump") for k, p in enumerate(sc.probes) if p.kind == "layers")


def read_layers(sc: Scenario, workdir: Path, engine: str, last_step: int) -> tuple:
    """The runs's :class:`LayerSeries`, one per layers probe, from its one-atom dumps of cell sums."""
    plan = layer_files.cell_plan(sc)
    if plan is None:
        return ()
    out = []
    for pc in plan.probes:
        path = workdir / layer_files.probe_file(pc.index, "dump")
        steps, cols, data = read_dump(path, engine)
        want = ["id", *(f"v_dx_lc{int(c)}" for c in pc.cells)]
        if cols != want or data.shape[1] != 1:
            raise ReadError(f"{path}: not this scene's layer sums (columns {cols[:4]}..., {data.shape[1]} atoms)")
        out.append(layer_files.series(sc, plan, pc, steps, data[:, 0, 1:], path, last_step))
    return tuple(out)



# ----------------------------------------------------------------------------- what the engine said
# Both codes print the same words: "Loop time of T on P procs for N steps with M atoms" after every
# `run` (even with `post no`), "Dangerous builds = N" in a run's statistics (a neighbour list rebuilt
# one step after the last one: an atom moved more than half the skin in a single step), "WARNING:"
# and "ERROR:" lines. `thermo_modify lost error` makes an atom that leaves a non-periodic boundary an
# ERROR "Lost atoms: original A current B".
_LOOP = re.compile(r"^Loop time of ([0-9.eE+-]+) on \d+ procs? for (\d+) steps", re.M)
_DANGEROUS = re.compile(r"^Dangerous builds\s*=\s*(\d+)", re.M)
_WARNING = re.compile(r"^WARNING: (.*?)(?: \([^()]*\.(?:cpp|h):\d+\))?\s*$", re.M)
_ERROR = re.compile(r"^ERROR(?: on proc \d+)?: (.*?)(?: \([^()]*\.(?:cpp|h):\d+\))?\s*$", re.M)
#: errors that mean the integration went wrong (a blow-up), not that the deck did
BLOW_UP_ERRORS = ("Lost atoms", "Out of range atoms", "Non-numeric atom coords", "Too many neighbor bins",
                  "Neighbor list overflow")
_SNAPSHOT = re.compile(r"ITEM: TIMESTEP\n(\d+)\nITEM: NUMBER OF ATOMS\n(\d+)")
_THERMO_ROW = re.compile(r"^\s*(\d+)\s+\d+\s+[-0-9.eE+]", re.M)
_RUN = re.compile(r"^run (\d+)", re.M)


def screen_text(workdir: Path) -> str:
    """The run's screen output (``stdout.log``; '' if there is none)."""
    try:
        return (Path(workdir) / "stdout.log").read_text(errors="replace")
    except OSError:
        return ""


def loop_time(workdir: Path) -> float | None:
    """Sum of the engine's "Loop time of ..." over every run of the deck [s] (None if it printed none)."""
    times = [float(t) for t, _ in _LOOP.findall(screen_text(workdir))]
    return float(sum(times)) if times else None


def first_short_snapshot(workdir: Path, n_atoms: int) -> int | None:
    """The first step at which a particle dump holds fewer than ``n_atoms`` atoms (None: never)."""
    first = None
    for path in sorted(Path(workdir).glob("probe*.dump")):
        try:
            text = path.read_text(errors="replace")
        except OSError:
            continue
        for step, n in _SNAPSHOT.findall(text):
            if int(n) < n_atoms:
                first = int(step) if first is None else min(first, int(step))
                break
    return first


def _bracket(before: str) -> str:
    """Where an error struck, from the screen output before it: after the last thermo row, within the
    `run N` command that printed it."""
    rows = [int(x) for x in _THERMO_ROW.findall(before)]
    runs = [int(x) for x in _RUN.findall(before)]
    if not rows:
        return ""
    return f"between step {rows[-1]} and step {rows[-1] + runs[-1]}" if runs else f"after step {rows[-1]}"


def log_events(sc: Scenario, workdir: Path, engine: str):
    """Blow-ups and warnings from the screen output and the dumps of a LIGGGHTS or LAMMPS run."""
    text = screen_text(workdir)
    events = []
    for msg in _ERROR.findall(text):
        if any(msg.startswith(k) for k in BLOW_UP_ERRORS):
            step = first_short_snapshot(workdir, len(sc.particles))
            where = f"at step {step}" if step is not None else _bracket(text[:text.find("ERROR")])
            events.append(EngineEvent(msg.split(":")[0].lower(), f"{engine}: {msg} {where}".strip(), step, True))
    dangerous = sum(int(n) for n in _DANGEROUS.findall(text))
    if dangerous:
        events.append(EngineEvent("dangerous builds", f"{engine}: {dangerous} dangerous neighbour list build(s): an "
                                  "atom moved more than half the skin in one step (contacts may be missed)"))
    for msg in dict.fromkeys(_WARNING.findall(text)):
        events.append(EngineEvent("warning", f"{engine}: WARNING: {msg}"))
    return events
