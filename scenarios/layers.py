"""Layer membership of a ``layers`` probe: which particles each layer holds, one definition for every engine.

A layer is the set of particles whose centre at step 0 lies in ``(lo, hi]`` along the probe's axis,
fixed for the run, less the particles the probe's ``exclude`` names (rattlers). Positions along
the axis are measured from the sample's bottom wall (the one facing +axis) and fractions are of the sample height, bottom wall to top wall (the one facing
-axis), both at step 0: for a scene loaded from a packing file, where the packing left the walls.
The harness computes the membership here once and hands it to each engine as data (particle ids).
"""

from __future__ import annotations

import math

import numpy as np

# the annotations name the model's LayersProbe, Scenario and Wall (scenarios/model.py) without importing
# them: the model runs these checks while it validates, so importing it here, even for types only, would
# be a cycle

#: a layer may stick out of the sample by this fraction of its height (the round-off of a fraction)
EDGE_TOLERANCE = 1e-9


def sample_walls(sc: "Scenario", axis: int) -> tuple["Wall", "Wall"]:
    """The bottom (normal +axis) and top (normal -axis) walls bounding the sample along ``axis``.

    Raises
    ------
    ValueError
        Unless there is exactly one of each, with the top above the bottom.
    """
    a = "xyz"[axis]
    bottom = [w for w in sc.walls if w.axis == axis and w.sign > 0]
    top = [w for w in sc.walls if w.axis == axis and w.sign < 0]
    if len(bottom) != 1 or len(top) != 1:
        raise ValueError(f"needs exactly one wall facing +{a} and one facing -{a} bounding the sample; the scene "
                         f"has {[w.name for w in bottom]} and {[w.name for w in top]}")
    if not top[0].offset > bottom[0].offset:
        raise ValueError(f"wall {top[0].name!r} (facing -{a}) is not above wall {bottom[0].name!r} (facing +{a})")
    return bottom[0], top[0]


def sample_span(sc: "Scenario", probe: "LayersProbe") -> tuple[float, float]:
    """Coordinates of the bottom and top walls along the probe's axis at step 0 [m]."""
    bottom, top = sample_walls(sc, probe.axis_index)
    return bottom.offset, top.offset


def layer_bounds(sc: "Scenario", probe: "LayersProbe") -> np.ndarray:
    """Shape (K, 2): every layer's (lo, hi] along the axis [m], slabs included whether empty or not."""
    lo, hi = sample_span(sc, probe)
    height = hi - lo
    if probe.slabs is not None:
        n = max(1, math.ceil(height / probe.slabs.width - EDGE_TOLERANCE))
        edges = lo + probe.slabs.width * np.arange(n + 1, dtype=float)
        edges[-1] = hi
        return np.column_stack([edges[:-1], edges[1:]])
    out = []
    for layer in probe.layers:
        c = lo + (layer.center if layer.center is not None else layer.center_fraction * height)
        h = layer.half_width if layer.half_width is not None else layer.half_width_fraction * height
        out.append((c - h, c + h))
    return np.array(out, dtype=float).reshape(-1, 2)


def in_layer(coordinate: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Membership mask: ``lo < coordinate <= hi``."""
    return (coordinate > lo) & (coordinate <= hi)


def resolve(sc: "Scenario", probe: "LayersProbe") -> tuple[np.ndarray, list[np.ndarray]]:
    """The probe's layers as (bounds (K, 2), per layer its particle indices, ascending).

    Slabs that hold no particle are left out; an explicit layer that holds none is kept (the
    scenario's checks refuse it).
    """
    bounds = layer_bounds(sc, probe)
    y = sc.positions()[:, probe.axis_index]
    keep = np.ones(len(y), bool)
    keep[[i for i in probe.exclude if i < len(y)]] = False
    members = [np.flatnonzero(in_layer(y, lo, hi) & keep) for lo, hi in bounds]
    if probe.slabs is not None:
        keep = [k for k, m in enumerate(members) if m.size]
        bounds, members = bounds[keep], [members[k] for k in keep]
    return bounds, members


def check_probe(sc: "Scenario", k: int, probe: "LayersProbe") -> None:
    """Raise ``ValueError`` (naming ``probes[k]``) for a layers probe the scene cannot have."""
    where = f"probes[{k}]"
    if sc.domain.periodic[probe.axis_index]:
        raise ValueError(f"{where}.axis = {probe.axis!r}: the domain is periodic along {probe.axis}; layers need a "
                         "non-periodic axis bounded by two walls normal to it")
    try:
        lo, hi = sample_span(sc, probe)
    except ValueError as exc:
        raise ValueError(f"{where}.axis = {probe.axis!r}: a layers probe {exc}") from None
    height = hi - lo
    n = len(sc.particles)
    bad = [i for i in probe.exclude if i >= n]
    if bad:
        raise ValueError(f"{where}.exclude holds particle index {bad[0]}: the scene has {n} particles (0..{n - 1})")
    if probe.slabs is not None and probe.slabs.width > height:
        raise ValueError(f"{where}.slabs.width = {probe.slabs.width!r} m is larger than the sample height "
                         f"{height!r} m (bottom wall to top wall along {probe.axis} at step 0)")
    if probe.layers is None:
        return
    bounds, members = resolve(sc, probe)
    tol = EDGE_TOLERANCE * height
    for j, ((a, b), m) in enumerate(zip(bounds.tolist(), members)):
        if a < lo - tol or b > hi + tol:
            raise ValueError(f"{where}.layers[{j}] = ({a!r}, {b!r}] m along {probe.axis} is outside the sample "
                             f"[{lo!r}, {hi!r}] m (bottom wall to top wall at step 0)")
        if m.size == 0:
            raise ValueError(f"{where}.layers[{j}] = ({a!r}, {b!r}] m along {probe.axis} holds no particle centre "
                             "at step 0; a layer must hold at least one")
