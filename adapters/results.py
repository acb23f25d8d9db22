"""The standard results tables every adapter returns, whatever engine produced them.

Canonical column names (SI units throughout):

``particles`` (one row per recorded step and particle)
    ``step`` (int), ``time`` [s], ``id`` (int, the particle's 0-based index in the scenario's
    ``particles`` list), ``x y z`` [m], ``vx vy vz`` [m/s], ``wx wy wz`` [rad/s] (angular
    velocity), ``fx fy fz`` [N] (total force on the particle at that step, contacts plus body
    forces), ``tx ty tz`` [N m] (total torque). Columns of fields a probe did not ask for are
    absent.

``walls`` (one row per recorded step and wall; may be empty)
    ``step``, ``time``, ``wall`` (the wall's name), ``position`` [m] (signed offset of the plane
    along its normal from where the scenario put it: positive is towards the particles), ``fx fy
    fz`` [N] (force the particles exert on the wall), and for staged scenes ``stage`` (its name).

``layers`` (scenes with ``kind = "layers"`` probes): one :class:`LayerSeries` per such probe, in
probe order: the mean position along the probe's axis of each group of particles chosen by their
position at step 0, sampled inside the engine every ``every`` steps (step 0 included).

``packings`` (staged scenes): stage name -> the neutral packing at the end of that stage
(:class:`demxval.scenarios.packing.Packing`), and ``meta["stages"]``: one dict per stage run, with
``name``, ``kind``, ``start_step``, ``end_step`` and ``ended_by`` ("until" or "duration").
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

PARTICLE_COLUMNS = (
    "step", "time", "id",
    "x", "y", "z", "vx", "vy", "vz", "wx", "wy", "wz",
    "fx", "fy", "fz", "tx", "ty", "tz",
)
WALL_COLUMNS = ("step", "time", "wall", "position", "fx", "fy", "fz")

#: probe field name -> the particle columns it produces
FIELD_COLUMNS = {
    "position": ("x", "y", "z"),
    "velocity": ("vx", "vy", "vz"),
    "angular_velocity": ("wx", "wy", "wz"),
    "force": ("fx", "fy", "fz"),
    "torque": ("tx", "ty", "tz"),
}


@dataclass(frozen=True)
class LayerSeries:
    """Mean positions of layers of particles along one axis, sampled inside the engine.

    Attributes
    ----------
    axis : int
        0, 1, 2: the axis the layers are stacked along and their positions are averaged on.
    step : numpy.ndarray
        Timestep of each sample, shape (T,), from 0, every ``every`` steps of the probe.
    time : numpy.ndarray
        ``step * dt`` [s], shape (T,).
    bounds : numpy.ndarray
        Shape (K, 2): each layer's (lo, hi] along ``axis`` in the starting state [m]; a particle
        belongs to a layer when its centre at step 0 lies in it, for the whole run.
    count : numpy.ndarray
        Shape (K,): particles in each layer (every layer holds at least one).
    position : numpy.ndarray
        Shape (T, K): number-weighted mean centre position of each layer's particles [m].
    """

    axis: int
    step: np.ndarray
    time: np.ndarray
    bounds: np.ndarray
    count: np.ndarray
    position: np.ndarray


@dataclass(frozen=True)
class Results:
    """Engine output in canonical form.

    Attributes
    ----------
    engine : str
        Adapter name that produced the tables.
    particles : pandas.DataFrame
        Per-step particle table, columns as in the module docstring, sorted by (step, id).
    walls : pandas.DataFrame
        Per-step wall table (possibly empty).
    meta : dict
        Engine version, timestep used, steps run and anything else the reader learnt.
    packings : dict
        Stage name -> :class:`demxval.scenarios.packing.Packing` (staged scenes).
    layers : tuple of LayerSeries
        One per ``layers`` probe, in probe order (see the module docstring).
    """

    engine: str
    particles: pd.DataFrame
    walls: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=list(WALL_COLUMNS)))
    meta: dict = field(default_factory=dict)
    packings: dict = field(default_factory=dict)
    layers: tuple[LayerSeries, ...] = ()

    def particle(self, pid: int) -> pd.DataFrame:
        """Rows of one particle, indexed from 0, sorted by step."""
        return self.particles[self.particles["id"] == pid].sort_values("step").reset_index(drop=True)
