"""Kratos driver output -> canonical :class:`Results` tables (full-step velocities, SI)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from ...scenarios import Scenario
from .. import staged, text
from ..layers import read_runner_layers
from ..base import ReadError
from ..results import FIELD_COLUMNS, PARTICLE_COLUMNS, WALL_COLUMNS, Results
from . import mapping
from .inputs import OUTPUTS

PARTICLE_RAW = ["step", "id", "x", "y", "z", "vx_half", "vy_half", "vz_half", "wx_half", "wy_half", "wz_half",
                "fx", "fy", "fz", "tx", "ty", "tz"]
VELOCITY_STAGGERING = (
    "full step: v(n) = v(n-1/2) + F(n) dt / (2 m), w(n) = w(n-1/2) + T(n) dt / (2 I), rebuilt from Kratos' "
    "Symplectic Euler (leapfrog) velocities (raw v(n-1/2), w(n-1/2) in kratos_particles.csv)"
)


def read_done(sc: Scenario, workdir: Path) -> dict:
    """The driver's done file, checked against the scene (steps, dt)."""
    return staged.read_done(sc, workdir / OUTPUTS["done"], "Kratos")


def particles(sc: Scenario, raw: pd.DataFrame, n_steps: int | None = None) -> pd.DataFrame:
    """Canonical particle table: time, full-step velocities, the probed fields."""
    ids = raw["id"].to_numpy(int)
    mass = np.array([sc.particle_mass(i) for i in range(len(sc.particles))])[ids]
    inertia = 0.4 * mass * sc.radii()[ids] ** 2  # solid sphere, as SphericParticle3D
    df = raw[["step", "id", "x", "y", "z", "fx", "fy", "fz", "tx", "ty", "tz"]].copy()
    df.insert(1, "time", raw["step"].to_numpy() * sc.dt)
    for k in "xyz":
        df[f"v{k}"] = mapping.kratos_full_step_velocity(raw[f"v{k}_half"].to_numpy(), raw[f"f{k}"].to_numpy(), mass, sc.dt)
        df[f"w{k}"] = mapping.kratos_full_step_velocity(raw[f"w{k}_half"].to_numpy(), raw[f"t{k}"].to_numpy(),
                                                        inertia, sc.dt)
    recorded = staged.recorded_steps(sc, "particles", n_steps=n_steps)
    df = df.drop(columns=[c for f, cols in FIELD_COLUMNS.items() if f not in recorded for c in cols])
    return df[[c for c in PARTICLE_COLUMNS if c in df.columns]].sort_values(["step", "id"]).reset_index(drop=True)


def walls(sc: Scenario, workdir: Path) -> pd.DataFrame:
    """Wall forces (the particles' push on each wall, summed over its faces' nodes)."""
    path = workdir / OUTPUTS["walls"]
    raw = text.read_csv(path, ["step", "wall", "fx", "fy", "fz"], engine="kratos")
    staged.check_rows(raw, path, staged.recorded_steps(sc, "walls", ("force",))["force"], len(sc.walls), "wall")
    names = np.array([w.name for w in sc.walls])
    df = pd.DataFrame({"step": raw["step"], "time": raw["step"] * sc.dt, "wall": names[raw["wall"].to_numpy(int)],
                       "position": 0.0, "fx": raw["fx"], "fy": raw["fy"], "fz": raw["fz"]})
    return df[list(WALL_COLUMNS)].sort_values(["step", "wall"]).reset_index(drop=True)


def engine_parameters(workdir: Path) -> dict:
    """The mapped parameters the run used, from its settings and materials files."""
    out = {}
    try:
        s = json.loads((workdir / "settings.json").read_text())
        out["damping_gamma"] = s.get("damping_gamma", "Kratos' fit of COEFFICIENT_OF_RESTITUTION")
        rel = json.loads((workdir / "MaterialsDEM.json").read_text())["material_relations"][0]["Variables"]
        out.update({k: rel[k] for k in ("COEFFICIENT_OF_RESTITUTION", "STATIC_FRICTION", "DYNAMIC_FRICTION")})
    except (FileNotFoundError, json.JSONDecodeError, KeyError, IndexError):
        pass
    return out


def read_results(sc: Scenario, workdir: Path, engine: str = "kratos") -> Results:
    """Canonical tables from the driver's CSV files; :class:`ReadError` if missing or garbled."""
    workdir = Path(workdir)
    done = read_done(sc, workdir)
    path = workdir / OUTPUTS["particles"]
    raw = text.read_csv(path, PARTICLE_RAW, engine=engine)
    steps = done["steps"]
    rec = staged.recorded_steps(sc, "particles", n_steps=steps)
    if rec:
        staged.check_rows(raw, path, np.unique(np.concatenate(list(rec.values()))), len(sc.particles), "id")
    meta = {"version": done.get("dem_version", ""), "dt": float(sc.dt), "n_steps": steps,
            "wall_time": done.get("wall_time_s"), "cpu_time": done.get("cpu_time_s"),
            "loop_time": done.get("wall_time_s"), "velocity_staggering": VELOCITY_STAGGERING,
            "engine_parameters": engine_parameters(workdir)}
    table = particles(sc, raw, n_steps=steps)
    layers = read_runner_layers(sc, workdir, engine, steps)
    if sc.stages:
        meta["stages"] = done["stages"]
        path = workdir / OUTPUTS["walls"]
        walls_table = staged.staged_walls_table(sc, text.read_csv(path, staged.STAGED_WALL_RAW, engine=engine), path,
                                                done["stages"])
        packings = staged.packings(sc, workdir / OUTPUTS["stages"], engine, meta["version"])
        return Results(engine, table, walls_table, meta=meta, packings=packings, layers=layers)
    if any(p.kind == "walls" for p in sc.probes):
        return Results(engine, table, walls(sc, workdir), meta=meta, layers=layers)
    return Results(engine, table, meta=meta, layers=layers)
