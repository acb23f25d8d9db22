"""The fixed-servo probe on a real engine (LIGGGHTS): a pressed lattice, whose axial modes the eigen-solve gives
exactly, probed with the servo wall held through the chirp and the ring-down."""

from __future__ import annotations

import numpy as np
import pytest
from engine_helpers import run
from packing_helpers import lattice

from demxval.adapters import get_adapter
from demxval.metrics.probe import broadband, ringdown_q
from demxval.metrics.resonance import normal_mode_prediction
from demxval.scenarios.packing import write_packing
from demxval.scenarios.probing import Broadband
from demxval.studies.resonance import ProbeProtocol, broadband_scene

#: a short probe (the test's cost): 0.1 + 0.05 ms of equilibration, a 10 -> 80 kHz chirp in 1 ms, 1.5 ms ring-down
PROTOCOL = ProbeProtocol(equilibrate=1e-4, settle=5e-5, shape_layers=6, hold_servo=True)
SHORT = Broadband(start=10e3, stop=80e3, duration=1e-3, ringdown=1.5e-3, velocity_amplitude=1e-4, sample_every=10)


@pytest.mark.slow
def test_the_held_servo_wall_stays_put_and_the_column_rings_as_fixed_fixed(liggghts, tmp_path):
    # overlap 9e-8: its Hertz pair force over a^2 is 55.8 kPa, the servo's 55 kPa within 1.5 %, so the servo
    # barely moves the wall in the equilibration and the held column is the packing file's (the eigen-solve's)
    sc, pk, _ = lattice(n=(4, 24, 4), delta=9e-8)
    path = write_packing(tmp_path / "lattice.json", pk)
    scene = broadband_scene(sc, path, SHORT, "lattice-fixed-servo", PROTOCOL)
    res, _ = run(get_adapter("liggghts"), liggghts, scene, tmp_path / "run")
    walls = res.walls[res.walls.wall == "bottom"]
    start = res.meta["stages"][2]["start_step"] * scene.dt  # the chirp's start
    held = walls[walls.time >= start].position.to_numpy()
    # the wall the chirp stages do not name does not move at all (a servo would follow the drive by ~1e-9 m)
    assert held.size > 10 and np.ptp(held) == 0.0
    b = broadband(scene, res)
    assert b.held and "lambda/2" in b.modes and b.comb is None
    f = b.modes["lambda/2"].peak.frequency
    exact = normal_mode_prediction(scene, path)["fixed"]["lambda/4"]  # the fixed family's first mode
    # the engine integrates the same Hertz network the eigen-solve linearises: within the study's 2 % target
    assert abs(f.value / exact - 1) < 0.02, (f.value, exact)
    rq = ringdown_q(scene, res, b)
    c = rq.components[rq.names.index("lambda/2")]
    assert c is not None and not c.at_bound and abs(c.frequency.value / exact - 1) < 0.02
    assert c.quality.value > 0 and np.isfinite(c.quality.uncertainty)
