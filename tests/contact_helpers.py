"""A scene the contact-table tests share (tests/test_contact_table.py, tests/test_kratos_contacts.py): a bead
sliding on the floor (its wall contact on the Coulomb cone) beside two resting ones (off it)."""

from __future__ import annotations

from demxval.scenarios import scenario_from_dict

#: the friction coefficient, the beads' radius [m] and gravity [m/s^2] of the scene
MU, R, G = 0.5, 3e-4, 9.81


def cone_scene(contacts=True, **stage):
    """Bead 0 slides along the floor at 0.05 m/s (friction decelerates it; it would roll after 2 v /
    (7 mu g) = 2.9 ms, the stage lasts 0.16 ms): its wall contact is on the cone. Bead 1 rests on the
    floor and bead 2 on bead 1, centres on one vertical: two contacts with no tangential force. All
    start touching with no overlap and settle under gravity (e = 0.5: they stay in contact)."""
    return scenario_from_dict({
        "meta": {"name": "cone-test"},
        "domain": {"lo": [0, -1e-3, 0], "hi": [4e-3, 4e-3, 2e-3], "periodic": [False, False, False]},
        "materials": [{"name": "glass", "youngs_modulus": 65e9, "poisson_ratio": 0.25, "density": 2500.0}],
        "particles": [{"position": [1e-3, R, 1e-3], "radius": R, "material": "glass", "velocity": [0.05, 0, 0]},
                      {"position": [3e-3, R, 1e-3], "radius": R, "material": "glass"},
                      {"position": [3e-3, 3 * R, 1e-3], "radius": R, "material": "glass"}],
        "walls": [{"name": "bottom", "point": [0, 0, 0], "normal": [0, 1, 0], "material": "glass"},
                  {"name": "top", "point": [0, 4e-3, 0], "normal": [0, -1, 0], "material": "glass"}],
        "contact": {"friction": MU, "damping": {"restitution": 0.5}},
        "gravity": {"acceleration": [0, -G, 0]},
        "timestep": {"value": 8e-8},
        "stages": [{"name": "slide", "kind": "relax", "duration": 2000 * 8e-8, "contacts": contacts, **stage}],
        "probes": [{"kind": "walls", "fields": ["force"], "every": 100}],
    }, "cone-test")
