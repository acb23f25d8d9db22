"""Layers probes in the engines: the harness's membership as disjoint cells that every engine sums over,
and the engines' cell sums read back as :class:`LayerSeries`.

The layers of all of a scene's layers probes (:mod:`demxval.scenarios.layers`), which may overlap,
cut the axis at their bounds into disjoint cells ``(e_i, e_i+1]``; a particle lies in at most one
cell, so one per-particle cell index (0: in no layer) tells every engine what to sum, in one pass:
per cell, the particles' centre coordinate along the axis, every ``every`` steps. A layer is a run of
consecutive cells, and its mean is the sum of its cells' sums over its particle count, taken here.
Only the cells some layer covers and some particle occupies are numbered (1..C, along the axis).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..scenarios import Scenario
from ..scenarios.layers import resolve
from .base import ReadError
from .results import LayerSeries
from .text import read_csv

#: the layer means at step 0 against the harness's means of the initial centres, relative to the size of
#: the coordinates: both are sums of the same doubles in other orders (1e-16); a particle in the wrong layer
#: moves a mean by ~ the layer width over its count (> 1e-6 of the height)
MEMBERSHIP_CHECK = 1e-9


@dataclass(frozen=True)
class ProbeCells:
    """One layers probe as cells: ``index`` in ``scenario.probes``, its ``every``, per layer its bounds,
    particle count and cell numbers, and ``cells``: the cells it reads (sorted), as its output's columns."""

    index: int
    every: int
    bounds: np.ndarray
    count: np.ndarray
    layer_cells: tuple[np.ndarray, ...]
    cells: np.ndarray
    members: tuple[np.ndarray, ...]


@dataclass(frozen=True)
class CellPlan:
    """The scene's cells: ``axis``, ``cell`` (per particle its cell number, 0 for none), ``n_cells`` C,
    and one :class:`ProbeCells` per layers probe, in probe order."""

    axis: int
    cell: np.ndarray
    n_cells: int
    probes: tuple[ProbeCells, ...]

    def members(self, c: int) -> np.ndarray:
        """Particle indices of cell ``c`` (1-based), ascending."""
        return np.flatnonzero(self.cell == c)


def cell_plan(sc: Scenario) -> CellPlan | None:
    """The cells of the scene's layers probes (None without one); see the module docstring."""
    found = [(k, p) for k, p in enumerate(sc.probes) if p.kind == "layers"]
    if not found:
        return None
    axis = found[0][1].axis_index
    resolved = [resolve(sc, p) for _, p in found]
    edges = np.unique(np.concatenate([b.ravel() for b, _ in resolved]))
    coordinate = sc.positions()[:, axis]
    raw = np.searchsorted(edges, coordinate, side="left") - 1  # edges[raw] < x <= edges[raw + 1]
    spans = [(np.searchsorted(edges, lo), np.searchsorted(edges, hi)) for b, _ in resolved for lo, hi in b]
    covered = np.zeros(len(edges), bool)
    for a, b in spans:
        covered[a:b] = True
    inside = (raw >= 0) & (raw < len(edges) - 1)
    inside[list(found[0][1].exclude)] = False  # left out of every layer (one set per scene: scenarios/checks.py)
    occupied = np.zeros(len(edges), bool)
    occupied[raw[inside]] = True
    number = np.cumsum(covered & occupied) * (covered & occupied)  # raw cell -> 1..C, 0 if not numbered
    cell = np.where(inside, number[np.clip(raw, 0, len(edges) - 1)], 0)
    probes = tuple(_probe_cells(k, p, bounds, members, edges, number)
                   for (k, p), (bounds, members) in zip(found, resolved))
    return CellPlan(axis, cell.astype(np.int64), int(number.max()), probes)


def _probe_cells(k: int, probe, bounds: np.ndarray, members: list[np.ndarray], edges: np.ndarray,
                 number: np.ndarray) -> ProbeCells:
    layer_cells = []
    for lo, hi in bounds:
        raw = number[np.searchsorted(edges, lo):np.searchsorted(edges, hi)]
        layer_cells.append(raw[raw > 0])
    cells = np.unique(np.concatenate(layer_cells))
    return ProbeCells(k, probe.every, bounds, np.array([m.size for m in members], np.int64), tuple(layer_cells),
                      cells, tuple(members))


def expected_steps(every: int, last_step: int) -> np.ndarray:
    """Sample steps of a probe: 0, every, 2 every, ... up to the last step run."""
    return np.arange(0, last_step + 1, every, dtype=np.int64)


def series(sc: Scenario, plan: CellPlan, pc: ProbeCells, steps: np.ndarray, sums: np.ndarray, path: Path,
           last_step: int) -> LayerSeries:
    """A probe's :class:`LayerSeries` from an engine's cell sums (rows: ``steps``; columns: ``pc.cells``).

    Raises
    ------
    ReadError
        If the steps are not the probe's every ``every``-th up to ``last_step``, the shape is not one
        column per cell, or the means at step 0 are not the harness's layers (another membership).
    """
    want = expected_steps(pc.every, last_step)
    if steps.shape != want.shape or not np.array_equal(steps, want):
        raise ReadError(f"{path}: {steps.size} layer samples up to step {int(steps[-1]) if steps.size else -1}, "
                        f"expected {want.size} (every {pc.every} up to {last_step}): incomplete or garbled output")
    if sums.shape != (want.size, pc.cells.size):
        raise ReadError(f"{path}: {sums.shape} cell sums, expected {(want.size, pc.cells.size)}")
    column = {int(c): j for j, c in enumerate(pc.cells)}
    total = np.column_stack([sums[:, [column[int(c)] for c in cells]].sum(axis=1) for cells in pc.layer_cells])
    position = total / pc.count
    _check_membership(sc, plan, pc, position[0], path)
    return LayerSeries(plan.axis, steps, steps * sc.dt, pc.bounds.copy(), pc.count.copy(), position)


def _check_membership(sc: Scenario, plan: CellPlan, pc: ProbeCells, first: np.ndarray, path: Path) -> None:
    """The engine's layer means at step 0 are the means of the initial centres of the harness's members."""
    if not np.isfinite(first).all():
        return  # a blown-up run: the harness reports it as such
    coordinate = sc.positions()[:, plan.axis]
    expect = np.array([coordinate[m].mean() for m in pc.members])
    scale = float(max(np.abs(pc.bounds).max(), np.ptp(pc.bounds)))
    bad = np.flatnonzero(np.abs(first - expect) > MEMBERSHIP_CHECK * scale)
    if bad.size:
        j = int(bad[0])
        raise ReadError(f"{path}: layer {j} starts at mean {first[j]!r} m, its {pc.count[j]} particles at "
                        f"{expect[j]!r} m: the engine summed another membership than the harness handed over")


def probe_file(k: int, suffix: str) -> str:
    """Output of layers probe ``k`` (index in ``scenario.probes``): ``layers<k>.<suffix>``."""
    return f"layers{k}.{suffix}"


def runner_settings(sc: Scenario) -> dict:
    """The Python runners' ``layers`` settings (``stage_rules.LayerFiles``): the axis, per cell (1..C)
    its particle indices, per probe its CSV file, ``every`` and cells ({} without layers probes)."""
    plan = cell_plan(sc)
    if plan is None:
        return {}
    probes = [{"file": probe_file(pc.index, "csv"), "every": pc.every, "cells": pc.cells.tolist()}
              for pc in plan.probes]
    cells = [plan.members(c).tolist() for c in range(1, plan.n_cells + 1)]
    return {"layers": {"axis": plan.axis, "cells": cells, "probes": probes}}


def runner_outputs(sc: Scenario) -> tuple[str, ...]:
    """The layer CSVs a Python runner writes."""
    return tuple(probe_file(k, "csv") for k, p in enumerate(sc.probes) if p.kind == "layers")


def runner_files(sc: Scenario, outputs: dict) -> dict:
    """Output key -> file name of what a Python runner (YADE's, Kratos') writes for ``sc``: from its ``outputs``
    table the particles and done files, the walls when a probe asks (a protocol always records them, and
    its stages' end states), and ``layers<k>`` per layers probe."""
    layers = {f"layers{k}": name for k, name in enumerate(runner_outputs(sc))}
    if sc.stages:
        return {**{k: outputs[k] for k in ("particles", "done", "walls", "stages")}, **layers}
    keys = ["particles", "done"] + (["walls"] if any(p.kind == "walls" for p in sc.probes) else [])
    return {**{k: outputs[k] for k in keys}, **layers}


def read_runner_layers(sc: Scenario, workdir: Path, engine: str, last_step: int) -> tuple[LayerSeries, ...]:
    """The :class:`LayerSeries` of a Python runner's layer CSVs (``step,c<cell>,...``)."""

    plan = cell_plan(sc)
    if plan is None:
        return ()
    out = []
    for pc in plan.probes:
        path = workdir / probe_file(pc.index, "csv")
        df = read_csv(path, ["step", *(f"c{int(c)}" for c in pc.cells)], engine=engine)
        try:
            steps, sums = df["step"].to_numpy(np.int64), df.drop(columns="step").to_numpy(float)
        except (ValueError, TypeError) as exc:
            raise ReadError(f"{path}: steps or cell sums are not numbers ({exc})") from None
        out.append(series(sc, plan, pc, steps, sums, path, last_step))
    return tuple(out)
