"""Scenes of the resonance engine tests: a driven packing (chirp between a damped settle and a ring-down)
with particle and layers probes, the same drive on a tiny walled lattice (pybullet has no periodic
boundaries), and a free bead under per-stage drag."""

from __future__ import annotations

import copy

import numpy as np

from demxval.scenarios import Scenario, scenario_from_dict

GLASS = {"name": "glass", "youngs_modulus": 65e9, "poisson_ratio": 0.25, "density": 2500.0}
#: the drive: a constant-velocity chirp from 5 to 60 kHz over 800 steps (a tenth of the 10 kHz mode's
#: period at the start, ~4 periods at the end), 1e-4 m/s: well inside the linear range (ENGINE-NOTES)
CHIRP = {"start": "5 kHz", "stop": "60 kHz", "velocity_amplitude": "1e-4 m/s"}
#: sampling of the particle dump and of the slabs; the two explicit layers sample at twice that
EVERY = 20


def drive_stages(dt: float, chirp: dict = CHIRP, settle_drag: str | None = "1e-4 kg/s") -> list[dict]:
    """A damped settle (stage drag), a chirp of the top wall, a ring-down with the wall where the chirp left it."""
    settle = {"name": "settle", "kind": "relax", "duration": 200 * dt, "record_every": 50}
    if settle_drag is not None:
        settle["drag"] = settle_drag
    return [settle,
            {"name": "chirp", "kind": "drive", "duration": 800 * dt, "record_every": 10,
             "walls": {"top": {"motion": {"chirp": chirp}}}},
            {"name": "ring", "kind": "relax", "duration": 300 * dt, "record_every": 10}]


def drive_probes(particles: bool = True, fractions=(0.2, 0.4)) -> list[dict]:
    """Slabs of 0.2 mm over the whole height (the paper's mode profile), two layers at ``fractions`` of the
    height (+- 0.2 mm; the paper's 0.2 and 0.4), and (``particles``) every centre at the slabs' sampling."""
    probes = [{"kind": "layers", "axis": "y", "every": EVERY, "slabs": {"width": "0.2 mm"}},
              {"kind": "layers", "axis": "y", "every": 2 * EVERY,
               "layers": [{"center_fraction": f, "half_width": "0.2 mm"} for f in fractions]}]
    return ([{"kind": "particles", "fields": ["position"], "every": EVERY}] if particles else []) + probes


def walled_lattice(n=(2, 5, 2), r=2.5e-4, delta=1e-7, **changes) -> Scenario:
    """A simple cubic lattice of ``n`` glass beads pressed (pair overlap ``delta``) into a box of six fixed
    walls, at rest: a tiny non-periodic packing for every engine. ``changes`` replace top-level sections."""
    a = 2 * r - delta
    w = delta / 2 ** (1 / 3)  # the wall overlap carrying a pair contact's Hertz force
    beads = [{"position": [r - w + i * a, r - w + j * a, r - w + k * a], "radius": r, "material": "glass"}
             for i in range(n[0]) for j in range(n[1]) for k in range(n[2])]
    hi = [2 * (r - w) + (m - 1) * a for m in n]
    walls = [{"name": nm, "point": p, "normal": nv, "material": "glass"} for nm, p, nv in (
        ("bottom", [0.0, 0.0, 0.0], [0, 1, 0]), ("top", [0.0, hi[1], 0.0], [0, -1, 0]),
        ("left", [0.0, 0.0, 0.0], [1, 0, 0]), ("right", [hi[0], 0.0, 0.0], [-1, 0, 0]),
        ("front", [0.0, 0.0, 0.0], [0, 0, 1]), ("back", [0.0, 0.0, hi[2]], [0, 0, -1]))]
    data = {
        "meta": {"name": "walled-lattice"},
        "domain": {"lo": [0.0, 0.0, 0.0], "hi": hi},
        "materials": [GLASS],
        "particles": beads,
        "walls": walls,
        "contact": {"friction": 0.22, "damping": {"restitution": 0.9501, "tensile": "clamped"}},
        "timestep": {"value": 8e-8, "impact_velocity": 0.1},  # 0.3 of the Rayleigh time
        "sources": [{"kind": "packing", "file": "lattice"}],  # starts in contact, as a packing does
        "stages": drive_stages(8e-8),
        "probes": drive_probes(fractions=(0.3, 0.5)),  # on the lattice's 2nd and 3rd layers
    }
    data.update(changes)
    return scenario_from_dict(data, "walled-lattice")


def free_bead(scene_drag: float = 1e-4, stage_drag: float | None = 1e-3) -> Scenario:
    """One bead crossing a box at 0.1 m/s under the scene's drag, then a stage with its own (``None``:
    none), then the scene's again (a stage without ``drag``), 1000 steps each; velocities at every step."""
    dt = 1e-7
    data = {
        "meta": {"name": "free-bead-drag"},
        "domain": {"lo": [0.0, 0.0, 0.0], "hi": [1e-2, 4e-3, 4e-3]},
        "materials": [GLASS],
        "particles": [{"position": [2e-3, 2e-3, 2e-3], "radius": 4e-4, "velocity": [0.1, 0.0, 0.0],
                       "material": "glass"}],
        "walls": [{"name": "bottom", "point": [0.0, 0.0, 0.0], "normal": [0, 1, 0], "material": "glass"},
                  {"name": "top", "point": [0.0, 4e-3, 0.0], "normal": [0, -1, 0], "material": "glass"}],
        "contact": {"friction": 0.22},
        "drag": {"coefficient": scene_drag},
        "timestep": {"value": dt, "impact_velocity": 0.1},
        "stages": [{"name": "scene", "kind": "relax", "duration": 1000 * dt},
                   {"name": "own", "kind": "relax", "duration": 1000 * dt,
                    **({} if stage_drag is None else {"drag": stage_drag})},
                   {"name": "again", "kind": "relax", "duration": 1000 * dt}],
        "probes": [{"kind": "particles", "fields": ["velocity"], "every": 1}],
    }
    return scenario_from_dict(data, "free-bead-drag")


def without_layers(sc: Scenario) -> Scenario:
    """The same scene without its layers probes (what a probe must not change)."""
    data = copy.deepcopy(sc.model_dump(mode="json"))
    data["probes"] = [p for p in data["probes"] if p["kind"] != "layers"]
    return scenario_from_dict(data, sc.meta.name)


def dump_means(sc: Scenario, results, probe_index: int, members) -> tuple[np.ndarray, np.ndarray]:
    """(steps, means (T, K)) of the layers' members computed by the harness from the particle dump."""
    from demxval.scenarios.layers import resolve

    probe = sc.probes[probe_index]
    if members is None:
        _, members = resolve(sc, probe)
    parts = results.particles
    steps = np.unique(parts["step"].to_numpy())
    steps = steps[steps % probe.every == 0]
    coordinate = "xyz"[probe.axis_index]
    means = []
    for s in steps:
        rows = parts[parts["step"] == s].sort_values("id")
        c = rows[coordinate].to_numpy()
        means.append([c[m].mean() for m in members])
    return steps, np.array(means)


#: bead centres of the column scene (y, m): one exactly on 1.5 mm, a layer boundary below
HEIGHTS = (0.5e-3, 1.2e-3, 1.5e-3, 2.0e-3, 2.6e-3, 3.3e-3, 4.1e-3)


def column(**changes) -> dict:
    """Seven beads stacked (not touching) between a bottom wall at y = 0 and a top wall at 5 mm, periodic
    in x and z, one drive stage; ``changes`` replace top-level sections."""
    beads = [{"position": [1e-3 + 1e-4 * (i % 2), y, 1e-3], "radius": 1e-4, "material": "glass"}
             for i, y in enumerate(HEIGHTS)]
    data = {
        "meta": {"name": "layers-column"},
        "domain": {"lo": [0.0, -1e-3, 0.0], "hi": [2e-3, 6e-3, 2e-3], "periodic": [True, False, True]},
        "materials": [GLASS],
        "particles": beads,
        "walls": [{"name": "bottom", "point": [0.0, 0.0, 0.0], "normal": [0, 1, 0], "material": "glass"},
                  {"name": "top", "point": [0.0, 5e-3, 0.0], "normal": [0, -1, 0], "material": "glass"}],
        "contact": {"friction": 0.22},
        "timestep": {"value": 8e-8},
        "stages": [{"name": "drive", "kind": "drive", "duration": 1e-4,
                    "walls": {"top": {"motion": {"amplitude": 1e-8, "frequency": 2e4}}}}],
        "probes": [{"kind": "walls", "fields": ["force"], "every": 100},
                   {"kind": "layers", "axis": "y", "every": 20,
                    "layers": [{"center_fraction": 0.25, "half_width": "0.3 mm"},
                               {"center": "2.3 mm", "half_width_fraction": 0.06}]}],
    }
    data.update(changes)
    return data
