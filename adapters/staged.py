"""Staged protocols stepped by a Python runner (YADE, pybullet): the protocol as settings data, and
the runner's stage records read back as :class:`Results` parts.

Both runners import the same rules (``engine_scripts/stage_rules.py``, copied into every job) and
take the same ``stages`` entry (per stage its most steps, wall-record interval, wall
controls with the servo gain resolved, until) and write the same outputs: a wall CSV with one row
per (stage, step, wall) (``step,stage,wall,position,fx,fy,fz``), and a JSON file with the stages
run (name, kind, start_step, end_step, ended_by) and each stage's end state (positions,
velocities, angular velocities, per wall its displacement vector and normal stress).
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from ..scenarios import Scenario
from ..scenarios.packing import Contacts, Packing, check_contacts
from .base import EngineEvent, ReadError
from .mapping import chirp_arguments, envelope_arguments

#: the contract's decisions (servo law, motion formula, until, stage end), shipped beside each runner
RULES = "stage_rules.py"
#: the wall-clock budget [s] a runner's watchdog stops at (the same name as in stage_rules.py)
BUDGET_ENV = "DEMXVAL_BUDGET_SECONDS"
#: columns of the runners' staged wall CSV
STAGED_WALL_RAW = ["step", "stage", "wall", "position", "fx", "fy", "fz"]


def rules_source() -> str:
    """Text of :data:`RULES`, as shipped in the package."""
    return (resources.files("demxval.adapters") / "engine_scripts" / RULES).read_text()


def control(sc: Scenario, name: str, ctl, stage) -> dict:
    """One wall's control in a stage as data: servo (gain resolved), motion (a chirp or an envelope with
    the stage's duration), or neither (held)."""
    k = [w.name for w in sc.walls].index(name)
    if ctl.servo is not None:
        s = ctl.servo
        return {"wall": k, "servo": {"stress": s.stress, "k": s.k, "max_velocity": s.max_velocity}}
    if ctl.motion is not None:
        m = ctl.motion
        motion = {"velocity": m.velocity, "tangential_velocity": list(m.tangential_velocity)}
        if m.amplitude > 0.0:
            motion.update(amplitude=m.amplitude, frequency=m.frequency)
        if m.envelope is not None:
            motion["envelope"] = envelope_arguments(m.envelope, stage.duration)
        if m.chirp is not None:
            motion["chirp"] = chirp_arguments(m.chirp, stage.duration)
        return {"wall": k, "motion": motion}
    return {"wall": k}


def record_every(sc: Scenario, st) -> int:
    """Steps between a stage's wall records: its ``record_every``, else stage_steps // 100 (>= 1)."""
    return st.record_every or max(1, sc.stage_steps(st) // 100)


def stages_settings(sc: Scenario) -> list[dict]:
    """The protocol as data: per stage its most steps, record interval, wall controls, until, in a
    scene with stage drag the drag coefficient acting in it (``drag``, 0.0: none), and ``contacts``
    (true) in a stage that asks for its contact table."""
    stages, drag = [], "stage.drag" in sc.features()
    for st in sc.stages:
        entry = {"name": st.name, "kind": st.kind, "steps": sc.stage_steps(st), "record_every": record_every(sc, st),
                 "walls": [control(sc, name, ctl, st) for name, ctl in sorted(st.walls.items())]}
        if st.until is not None:
            entry["until"] = st.until.model_dump(exclude_none=True)
        if drag:
            entry["drag"] = sc.stage_drag(st) or 0.0
        if st.contacts is not None:
            entry["contacts"] = True
        stages.append(entry)
    return stages


def read_done(sc: Scenario, path: Path, label: str) -> dict:
    """A Python runner's done file (``path``), checked against the scene: the stages it ended (or the
    steps it ran, for a scene without stages) and its dt; ``ReadError`` naming the file otherwise.
    ``label`` names the engine in the messages."""
    try:
        done = json.loads(path.read_text())
    except FileNotFoundError:
        raise ReadError(f"{path} missing: the {label} run did not complete") from None
    except json.JSONDecodeError as exc:
        raise ReadError(f"{path} is not JSON: {exc}") from None
    if sc.stages:
        check_stages(sc, done, path)
    elif done.get("steps") != sc.n_steps:
        raise ReadError(f"{path}: {done.get('steps')!r} steps run, the scene needs {sc.n_steps}")
    if done.get("dt") != sc.dt:
        raise ReadError(f"{path}: {label} ran at dt = {done.get('dt')!r} s, the scene has {sc.dt!r} s")
    return done


def check_stages(sc: Scenario, done: dict, path: Path) -> None:
    """The stages a run reports: all of the scene's, in order, contiguous, none over its duration."""
    stages = done.get("stages")
    names = [st.name for st in sc.stages]
    if not isinstance(stages, list) or [st.get("name") for st in stages] != names:
        raise ReadError(f"{path}: stages {stages!r} are not the scene's {names}")
    start = 0
    for st, spec in zip(stages, sc.stages):
        steps = st["end_step"] - st["start_step"]
        most = sc.stage_steps(spec)
        if st["start_step"] != start or not 0 < steps <= most or st["ended_by"] not in ("until", "duration"):
            raise ReadError(f"{path}: stage {st!r} does not follow on at step {start} within {most} steps")
        start = st["end_step"]
    if done.get("steps") != start:
        raise ReadError(f"{path}: {done.get('steps')!r} steps run, the stages end at {start}")


def staged_walls_table(sc: Scenario, raw: pd.DataFrame, path: Path, stages: list[dict]) -> pd.DataFrame:
    """Wall rows of a protocol, per stage: its start (the previous stage's end), every record_every-th
    step and its end, with the stage's name (as the LIGGGHTS adapter gives them)."""
    expect = []
    for k, (st, spec) in enumerate(zip(stages, sc.stages)):
        local = np.arange(0, st["end_step"] - st["start_step"] + 1, record_every(sc, spec))
        expect += [(k, s, j) for s in sorted(set((st["start_step"] + local).tolist()) | {st["end_step"]})
                   for j in range(len(sc.walls))]
    got = list(zip(raw["stage"].astype(int), raw["step"].astype(int), raw["wall"].astype(int)))
    if got != expect:
        raise ReadError(f"{path}: {len(got)} rows, expected {len(expect)} (stage, step, wall) records of the "
                        f"stages run (truncated run?)")
    names, stage_names = np.array([w.name for w in sc.walls]), np.array([st["name"] for st in stages])
    df = pd.DataFrame({"step": raw["step"], "time": raw["step"] * sc.dt, "wall": names[raw["wall"].to_numpy(int)],
                       "position": raw["position"], "fx": raw["fx"], "fy": raw["fy"], "fz": raw["fz"],
                       "stage": stage_names[raw["stage"].to_numpy(int)]})
    return df.reset_index(drop=True)


def packings(sc: Scenario, path: Path, engine: str, version: str) -> dict:
    """Stage name -> the neutral packing at that stage's end, from the runner's end states."""
    try:
        states = json.loads(path.read_text())["states"]
        out = {st["stage"]: _packing(sc, st, engine, version) for st in states}
    except FileNotFoundError:
        raise ReadError(f"{path} missing: the {engine} run kept no stage end states") from None
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ReadError(f"{path} is garbled: {exc!r}") from None
    if list(out) != [st.name for st in sc.stages]:
        raise ReadError(f"{path}: end states of stages {list(out)}, the scene has {[st.name for st in sc.stages]}")
    return out


def _packing(sc: Scenario, st: dict, engine: str, version: str):
    """One stage's end state as a :class:`Packing` (``ValueError`` if its arrays do not fit the scene)."""
    n = len(sc.particles)
    arrays = {k: np.array(st[k], dtype=float) for k in ("position", "velocity", "angular_velocity")}
    if any(a.shape != (n, 3) for a in arrays.values()) or len(st["walls"]) != len(sc.walls):
        raise ValueError(f"stage {st['stage']!r} holds {arrays['position'].shape} positions for {n} particles")
    walls = [{"name": w.name, "point": [p + d for p, d in zip(w.point, ws["displacement"])],
              "normal": list(w.normal), "stress": ws["stress"]} for w, ws in zip(sc.walls, st["walls"])]
    meta = {"scenario": sc.content_hash(), "scenario_name": sc.meta.name, "engine": engine,
            "engine_version": version, "stage": st["stage"], "step": st["step"], "time": st["step"] * sc.dt}
    spec = next(s for s in sc.stages if s.name == st["stage"])
    contacts = None if spec.contacts is None else _contacts(sc, st["contacts"])
    return Packing(np.array(sc.domain.lo, float), np.array(sc.domain.hi, float), tuple(sc.domain.periodic),
                   [p.material for p in sc.particles], sc.radii(), arrays["position"], arrays["velocity"],
                   arrays["angular_velocity"], walls, meta, contacts)


def _contacts(sc: Scenario, rows) -> Contacts:
    """A runner's contact rows ``[i, j, |Fn|, |Ft|]`` (j = -1 - wall index) as the packing's table,
    sorted by (i, j) with i < j; ``ValueError`` if they do not fit the scene."""
    a = np.array(rows, dtype=float).reshape(-1, 4)
    i, j = a[:, 0].astype(np.int64), a[:, 1].astype(np.int64)
    lo, hi = np.where(j >= 0, np.minimum(i, j), i), np.where(j >= 0, np.maximum(i, j), j)
    order = np.lexsort((hi, lo))
    return check_contacts(Contacts(lo[order], hi[order], a[order, 2], a[order, 3]), len(sc.particles), len(sc.walls))


def runner_events(done_file: Path, engine: str) -> list[EngineEvent]:
    """A Python runner's watchdog verdict in its done file: "blew up: ..." or "stalled: ..." (else none).

    Shared by the YADE and pybullet adapters (both runners use ``stage_rules.Watchdog``).
    """
    try:
        done = json.loads(Path(done_file).read_text())
    except (OSError, ValueError):
        return []
    status = str(done.get("status", "ok"))
    if status == "ok":
        return []
    kind = status.split(":")[0]
    return [EngineEvent(kind, f"{engine}: {status}", done.get("step"), kind == "blew up")]


# ----------------------------------------------------------------------------- reading a runner's tables
def recorded_steps(sc: Scenario, kind: str, fields=None, n_steps: int | None = None) -> dict[str, np.ndarray]:
    """Field -> the steps some probe of ``kind`` records it at, up to ``n_steps`` (the steps run: a protocol's
    stages may end early; default the scene's)."""
    steps = np.arange((sc.n_steps if n_steps is None else n_steps) + 1)
    out: dict[str, np.ndarray] = {}
    for p in sc.probes:
        if p.kind == kind:
            for f in (p.fields if fields is None else fields):
                hit = steps[steps % p.every == 0]
                out[f] = np.union1d(out.get(f, hit), hit)
    return out


def check_rows(df: pd.DataFrame, path: Path, steps: np.ndarray, n: int, key: str) -> None:
    """Every recorded step has exactly one row per particle (or wall): else the run was truncated."""
    ok = len(df) == len(steps) * n and np.array_equal(np.unique(df["step"]), steps)
    ok = ok and not df.duplicated(["step", key]).any() and np.array_equal(np.sort(df[key].unique()), np.arange(n))
    if not ok:
        raise ReadError(f"{path}: rows do not cover steps {steps[:3]}... x {n} {key}s (truncated run?)")
