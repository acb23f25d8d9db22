"""Helpers shared by the run-store and backend tests (and the harness they kill): small real-engine
matrices and an honest launch counter."""

from __future__ import annotations

import json
import stat
from pathlib import Path

from demxval.scenarios import load_scenario
from demxval.matrix import Cell
from demxval.scenarios.transforms import at_fraction

#: timesteps (fractions of the Hertz contact time) that make distinct runs of one scene
FRACTIONS = (1 / 25, 1 / 50, 1 / 100, 1 / 200, 1 / 400, 1 / 800)


def pair_cells(n_per_scene: int = 3, scenes=("pair-elastic", "plane-elastic"), engine: str = "liggghts") -> list[Cell]:
    """``n_per_scene`` timesteps of each scene on one engine: distinct, real, ~0.2 s LIGGGHTS runs."""
    return [Cell(at_fraction(load_scenario(name), f), engine) for name in scenes for f in FRACTIONS[:n_per_scene]]


def counting_engine(tmp: Path, real_argv: tuple[str, ...], monkeypatch) -> Path:
    """Point $DEMXVAL_LIGGGHTS at a wrapper that appends a line to a counter file for every engine
    run (``-in`` given; not for version probes) and then execs the real LIGGGHTS (starved of memory
    for the :func:`failing_scene`). Returns the
    counter file; :func:`launches` reads it."""
    counter = tmp / "launches.txt"
    script = tmp / "liggghts-counting"
    script.write_text("#!/bin/sh\n"
                      'case " $* " in *" -in "*) echo "$$ $PWD" >> "$DEMXVAL_TEST_COUNTER";; esac\n'
                      f'case "$PWD" in *{STARVED}*) ulimit -v 60000;; esac\n'
                      f'exec {" ".join(real_argv)} "$@"\n')
    script.chmod(script.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
    monkeypatch.setenv("DEMXVAL_LIGGGHTS", str(script))
    monkeypatch.setenv("DEMXVAL_TEST_COUNTER", str(counter))
    return counter


def launches(counter: Path) -> int:
    """Engine runs started so far (0 if none)."""
    return len(counter.read_text().splitlines()) if counter.exists() else 0


def frames(outcomes) -> dict:
    """key -> particle table of every outcome (all must be ok)."""
    bad = [(o.scenario.meta.name, o.record.status, o.record.message) for o in outcomes if not o.ok]
    assert not bad, bad
    return {o.key: o.results.particles for o in outcomes}


#: the scene name whose runs :func:`counting_engine` starves of memory
STARVED = "pair-starved"


def failing_scene():
    """A scene LIGGGHTS accepts but whose run really crashes: :func:`counting_engine` starts LIGGGHTS
    for it under a 60 MB address-space limit (``ulimit -v``), so MPI's start-up aborts and LIGGGHTS
    exits with code 1 before its first step, as on a machine out of memory. No input check can
    foresee that (an input LIGGGHTS refuses is refused before any run: the adapters' ``limits``);
    a blow-up, such as beads leaving the box, is a final result that the store keeps instead
    (:attr:`demxval.status.Status.final`)."""
    return at_fraction(load_scenario("pair-damped"), 1 / 50).with_changes(meta={"name": STARVED})


def strict_json(path: Path):
    """A report's results.json parsed as RFC 8259 JSON: a bare NaN, Infinity or -Infinity (what
    ``json.dumps`` writes for a non-finite float, and a browser's ``JSON.parse`` refuses) raises."""
    def refuse(word):
        raise ValueError(f"{path}: {word} is not JSON (RFC 8259): a missing value must be null")

    return json.loads(Path(path).read_text(), parse_constant=refuse)
